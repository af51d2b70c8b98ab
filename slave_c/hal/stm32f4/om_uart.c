/* om_uart.c - om_uart.h on the STM32F4 USARTs (register level). */
#include "om_uart.h"

#include <stdbool.h>

#include "om_board.h"
#include "stm32f4_regs.h"

typedef struct {
    om_usart_t *regs;
    uint8_t rx[OM_UART_RX_RING];
    uint8_t tx[OM_UART_TX_RING];
    volatile uint32_t rx_head, rx_tail; /* head: the interrupt writes; tail: the reader */
    volatile uint32_t tx_head, tx_tail; /* head: the writer; tail: the interrupt */
    volatile uint32_t overruns;
    volatile int64_t rx_time;
    bool open;
} om_uart_port_t;

/* Two ports at most in an image (the link and, on QEMU, the sim HAL): slots by USART number. */
static om_uart_port_t g_port[2];
static uint8_t g_usart_of[2];

static om_uart_port_t *om_port(uint8_t usart) {
    for (unsigned i = 0; i < 2u; i++) {
        if (g_port[i].open && g_usart_of[i] == usart) {
            return &g_port[i];
        }
    }
    return NULL;
}

int om_uart_open(uint8_t usart, uint32_t baud, om_pin_t tx, om_pin_t rx) {
    om_usart_t *regs;
    uint32_t pclk;
    int irq;
    switch (usart) {
    case 1: regs = OM_USART1; pclk = OM_BOARD_PCLK2_HZ; irq = OM_IRQ_USART1; OM_RCC->APB2ENR |= OM_RCC_APB2ENR_USART1EN; break;
    case 2: regs = OM_USART2; pclk = OM_BOARD_PCLK1_HZ; irq = OM_IRQ_USART2; OM_RCC->APB1ENR |= OM_RCC_APB1ENR_USART2EN; break;
    case 6: regs = OM_USART6; pclk = OM_BOARD_PCLK2_HZ; irq = OM_IRQ_USART6; OM_RCC->APB2ENR |= OM_RCC_APB2ENR_USART6EN; break;
    default: return -1;
    }
    om_uart_port_t *p = om_port(usart);
    if (p == NULL) {
        unsigned i = g_port[0].open ? 1u : 0u;
        if (g_port[i].open) {
            return -1;
        }
        p = &g_port[i];
        g_usart_of[i] = usart;
    }
    om_board_pin_af(tx);
    om_board_pin_af(rx);
    regs->CR1 = 0u;
    p->regs = regs;
    p->rx_head = p->rx_tail = p->tx_head = p->tx_tail = 0u;
    p->open = true;
    regs->BRR = (pclk + baud / 2u) / baud; /* oversampling 16: mantissa.fraction = pclk / baud */
    regs->CR2 = 0u;
    regs->CR3 = 0u;
    regs->CR1 = OM_USART_CR1_UE | OM_USART_CR1_TE | OM_USART_CR1_RE | OM_USART_CR1_RXNEIE;
    OM_NVIC_ISER[irq >> 5] = 1u << (irq & 31);
    return 0;
}

size_t om_uart_write(uint8_t usart, const uint8_t *src, size_t n) {
    om_uart_port_t *p = om_port(usart);
    if (p == NULL) {
        return 0u;
    }
    size_t k = 0;
    /* An idle transmitter takes bytes straight away (QEMU's model sends at once and keeps TXE
     * set, and raises no TXE interrupt when TXEIE is set: its ring would never drain). */
    om_board_lock();
    while (k < n && p->tx_head == p->tx_tail && (p->regs->SR & OM_USART_SR_TXE) != 0u) {
        p->regs->DR = src[k++];
    }
    om_board_unlock();
    uint32_t head = p->tx_head;
    while (k < n && head - p->tx_tail < OM_UART_TX_RING) {
        p->tx[head & (OM_UART_TX_RING - 1u)] = src[k++];
        head++;
    }
    p->tx_head = head;
    if (k > 0u) {
        p->regs->CR1 |= OM_USART_CR1_TXEIE; /* the interrupt sends them */
    }
    return k;
}

size_t om_uart_read(uint8_t usart, uint8_t *dst, size_t cap) {
    om_uart_port_t *p = om_port(usart);
    if (p == NULL) {
        return 0u;
    }
    size_t k = 0;
    uint32_t tail = p->rx_tail;
    while (k < cap && tail != p->rx_head) {
        dst[k++] = p->rx[tail & (OM_UART_RX_RING - 1u)];
        tail++;
    }
    p->rx_tail = tail;
    return k;
}

size_t om_uart_rx_pending(uint8_t usart) {
    const om_uart_port_t *p = om_port(usart);
    return p == NULL ? 0u : (size_t)(p->rx_head - p->rx_tail);
}

int64_t om_uart_rx_time(uint8_t usart) {
    const om_uart_port_t *p = om_port(usart);
    return p == NULL ? 0 : p->rx_time;
}

uint32_t om_uart_overruns(uint8_t usart) {
    const om_uart_port_t *p = om_port(usart);
    return p == NULL ? 0u : p->overruns;
}

static void om_uart_isr(om_uart_port_t *p) {
    om_usart_t *r = p->regs;
    uint32_t sr = r->SR;
    /* One byte per entry: with QEMU's mux=off that is all there is, and on a real part the next
     * byte raises RXNE again; a loop here could starve the main loop on a fast line. */
    if ((sr & (OM_USART_SR_RXNE | OM_USART_SR_ORE)) != 0u) {
        const uint8_t b = (uint8_t)r->DR; /* reading SR then DR clears ORE too */
        if ((sr & OM_USART_SR_ORE) != 0u) {
            p->overruns++;
        }
        const uint32_t head = p->rx_head;
        if (head - p->rx_tail < OM_UART_RX_RING) {
            p->rx[head & (OM_UART_RX_RING - 1u)] = b;
            p->rx_head = head + 1u;
        } else {
            p->overruns++;
        }
        om_board_entropy_stir(b);
        p->rx_time = om_board_now_ns();
    }
    if ((sr & OM_USART_SR_TXE) != 0u && (r->CR1 & OM_USART_CR1_TXEIE) != 0u) {
        const uint32_t tail = p->tx_tail;
        if (tail == p->tx_head) {
            r->CR1 &= ~OM_USART_CR1_TXEIE;
        } else {
            r->DR = p->tx[tail & (OM_UART_TX_RING - 1u)];
            p->tx_tail = tail + 1u;
        }
    }
}

void USART1_IRQHandler(void);
void USART2_IRQHandler(void);
void USART6_IRQHandler(void);

static void om_uart_dispatch(uint8_t usart) {
    om_uart_port_t *p = om_port(usart);
    if (p != NULL) {
        om_uart_isr(p);
    }
}

void USART1_IRQHandler(void) { om_uart_dispatch(1u); }
void USART2_IRQHandler(void) { om_uart_dispatch(2u); }
void USART6_IRQHandler(void) { om_uart_dispatch(6u); }
